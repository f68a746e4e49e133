/* The few STM32F446 registers the board port uses, from the reference manual RM0390
 * (register maps of sections 6, 7, 8, 13, 18, 19, 25, 30) and the Cortex-M4 generic user
 * guide.  No vendor header is packaged for Debian, and a port needs only these. */
#ifndef STM32F446_H
#define STM32F446_H

#include <stdint.h>

#define REG volatile uint32_t

typedef struct {                       /* RCC, 0x4002 3800 */
    REG CR, PLLCFGR, CFGR, CIR, AHB1RSTR, AHB2RSTR, AHB3RSTR, _r0, APB1RSTR, APB2RSTR;
    REG _r1[2];
    REG AHB1ENR, AHB2ENR, AHB3ENR, _r2, APB1ENR, APB2ENR;
    REG _r3[2];
    REG AHB1LPENR, AHB2LPENR, AHB3LPENR, _r4, APB1LPENR, APB2LPENR;
    REG _r5[2];
    REG BDCR, CSR;
} rcc_t;
#define RCC ((rcc_t *)0x40023800u)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_HSEBYP (1u << 18)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR_SRC_HSE (1u << 22)
#define RCC_CFGR_SW_PLL 2u
#define RCC_CFGR_SWS_MASK (3u << 2)
#define RCC_CFGR_SWS_PLL (2u << 2)
#define RCC_CFGR_PPRE1_DIV4 (5u << 10)
#define RCC_CFGR_PPRE2_DIV2 (4u << 13)
#define RCC_AHB1ENR_GPIOA (1u << 0)
#define RCC_AHB1ENR_GPIOB (1u << 1)
#define RCC_APB1ENR_TIM2 (1u << 0)
#define RCC_APB1ENR_TIM3 (1u << 1)
#define RCC_APB1ENR_TIM5 (1u << 3)
#define RCC_APB1ENR_USART2 (1u << 17)
#define RCC_APB1ENR_CAN1 (1u << 25)
#define RCC_APB1ENR_PWR (1u << 28)
#define RCC_APB2ENR_ADC1 (1u << 8)

typedef struct { REG ACR, KEYR, OPTKEYR, SR, CR, OPTCR; } flash_t;    /* 0x4002 3C00 */
#define FLASH ((flash_t *)0x40023C00u)
#define FLASH_ACR_LATENCY_5WS 5u
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)

typedef struct { REG CR, CSR; } pwr_t;                                 /* 0x4000 7000 */
#define PWR ((pwr_t *)0x40007000u)
#define PWR_CR_VOS_SCALE1 (3u << 14)

typedef struct { REG MODER, OTYPER, OSPEEDR, PUPDR, IDR, ODR, BSRR, LCKR, AFR[2]; } gpio_t;
#define GPIOA ((gpio_t *)0x40020000u)
#define GPIOB ((gpio_t *)0x40020400u)
#define GPIO_MODE_OUT 1u
#define GPIO_MODE_AF 2u
#define GPIO_MODE_ANALOG 3u

typedef struct {                       /* TIM2..TIM5 */
    REG CR1, CR2, SMCR, DIER, SR, EGR, CCMR1, CCMR2, CCER, CNT, PSC, ARR, RCR;
    REG CCR1, CCR2, CCR3, CCR4, BDTR, DCR, DMAR, OR;
} tim_t;
#define TIM2 ((tim_t *)0x40000000u)
#define TIM3 ((tim_t *)0x40000400u)
#define TIM5 ((tim_t *)0x40000C00u)
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_EGR_UG (1u << 0)
#define TIM_SMCR_SMS_ENCODER3 3u
#define TIM_CCMR1_CC1S_TI1 (1u << 0)
#define TIM_CCMR1_IC1F(n) ((uint32_t)(n) << 4)
#define TIM_CCMR1_CC2S_TI2 (1u << 8)
#define TIM_CCMR1_IC2F(n) ((uint32_t)(n) << 12)
#define TIM_CCMR1_OC1PE (1u << 3)
#define TIM_CCMR1_OC1M_PWM1 (6u << 4)
#define TIM_CCMR1_OC2PE (1u << 11)
#define TIM_CCMR1_OC2M_PWM1 (6u << 12)
#define TIM_CCER_CC1E (1u << 0)
#define TIM_CCER_CC2E (1u << 4)

typedef struct { REG SR, DR, BRR, CR1, CR2, CR3, GTPR; } usart_t;      /* 0x4000 4400 */
#define USART2 ((usart_t *)0x40004400u)
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_UE (1u << 13)

typedef struct { REG TIR, TDTR, TDLR, TDHR; } can_tx_mailbox_t;
typedef struct { REG RIR, RDTR, RDLR, RDHR; } can_rx_mailbox_t;
typedef struct { REG FR1, FR2; } can_filter_t;
typedef struct {                       /* bxCAN1, 0x4000 6400 */
    REG MCR, MSR, TSR, RF0R, RF1R, IER, ESR, BTR;
    REG _r0[88];
    can_tx_mailbox_t TX[3];            /* 0x180 */
    can_rx_mailbox_t RX[2];            /* 0x1B0 */
    REG _r1[12];
    REG FMR, FM1R, _r2, FS1R, _r3, FFA1R, _r4, FA1R;   /* 0x200 */
    REG _r5[8];
    can_filter_t FILTER[28];           /* 0x240 */
} can_t;
#define CAN1 ((can_t *)0x40006400u)
#define CAN_MCR_INRQ (1u << 0)
#define CAN_MCR_SLEEP (1u << 1)
#define CAN_MCR_TXFP (1u << 2)
#define CAN_MCR_ABOM (1u << 6)
#define CAN_MSR_INAK (1u << 0)
#define CAN_TSR_TME(n) (1u << (26 + (n)))
#define CAN_RF0R_FMP0 3u
#define CAN_RF0R_FOVR0 (1u << 4)
#define CAN_RF0R_RFOM0 (1u << 5)
#define CAN_IER_FMPIE0 (1u << 1)
#define CAN_BTR(brp, ts1, ts2, sjw) \
    ((uint32_t)((brp) - 1u) | (uint32_t)((ts1) - 1u) << 16 | (uint32_t)((ts2) - 1u) << 20 | \
     (uint32_t)((sjw) - 1u) << 24)
#define CAN_TIR_TXRQ (1u << 0)
#define CAN_TIR_IDE (1u << 2)
#define CAN_RIR_RTR (1u << 1)
#define CAN_RIR_IDE (1u << 2)
#define CAN_FMR_FINIT (1u << 0)

typedef struct {                       /* ADC1, 0x4001 2000 */
    REG SR, CR1, CR2, SMPR1, SMPR2, JOFR[4], HTR, LTR, SQR1, SQR2, SQR3, JSQR, JDR[4], DR;
} adc_t;
#define ADC1 ((adc_t *)0x40012000u)
#define ADC_CCR (*(REG *)0x40012304u)
#define ADC_CCR_ADCPRE_DIV4 (1u << 16)
#define ADC_SR_EOC (1u << 1)
#define ADC_CR2_ADON (1u << 0)
#define ADC_CR2_SWSTART (1u << 30)

typedef struct { REG KR, PR, RLR, SR; } iwdg_t;                        /* 0x4000 3000 */
#define IWDG ((iwdg_t *)0x40003000u)
#define DBGMCU_APB1_FZ (*(REG *)0xE0042008u)
#define DBGMCU_APB1_FZ_IWDG (1u << 12)

typedef struct { REG CTRL, LOAD, VAL, CALIB; } systick_t;              /* 0xE000 E010 */
#define SYSTICK ((systick_t *)0xE000E010u)
#define NVIC_ISER ((REG *)0xE000E100u)
#define NVIC_IPR ((volatile uint8_t *)0xE000E400u)
#define SCB_VTOR (*(REG *)0xE000ED08u)
#define SCB_CPACR (*(REG *)0xE000ED88u)

#define IRQ_CAN1_RX0 20u
#define IRQ_USART2 38u
#define IRQ_COUNT 97u

#endif
