/* Reset and the vector table of the STM32F446 (RM0390, table 38): copy .data, zero .bss,
 * enable the FPU, then main().  A fault handler turns the heaters off and opens the relay, then waits for
 * the watchdog's reset. */
#include <stdint.h>
#include <string.h>

#include "board.h"
#include "stm32f446.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void Fault_Handler(void);
void SysTick_Handler(void);
void CAN1_RX0_IRQHandler(void);
void USART2_IRQHandler(void);

void Reset_Handler(void)
{
    SCB_CPACR |= 15u << 20;            /* the FPU (CP10, CP11), before any float instruction */
    __asm volatile("dsb\n\tisb" ::: "memory");
    memcpy(&_sdata, &_sidata, (size_t)((char *)&_edata - (char *)&_sdata));
    memset(&_sbss, 0, (size_t)((char *)&_ebss - (char *)&_sbss));
    main();
    Fault_Handler();
}

void Default_Handler(void)
{
    Fault_Handler();
}

void Fault_Handler(void)
{
    board_safe_outputs();
    for (;;) {
    }
}

typedef void (*vector_t)(void);
#define EXC(n) ((n) + 16u)             /* IRQ n's slot */

__attribute__((section(".isr_vector"), used))
static const vector_t vectors[16u + IRQ_COUNT] = {
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = Fault_Handler,               /* NMI */
    [3] = Fault_Handler,               /* HardFault */
    [4] = Fault_Handler,               /* MemManage */
    [5] = Fault_Handler,               /* BusFault */
    [6] = Fault_Handler,               /* UsageFault */
    [11] = Default_Handler,            /* SVCall */
    [12] = Default_Handler,            /* DebugMonitor */
    [14] = Default_Handler,            /* PendSV */
    [15] = SysTick_Handler,
    [EXC(IRQ_CAN1_RX0)] = CAN1_RX0_IRQHandler,
    [EXC(IRQ_USART2)] = USART2_IRQHandler,
};
